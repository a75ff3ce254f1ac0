"""Conformance: the CPython host end against the MicroPython controller end, as a real
``micropython`` process over a loopback socket, through a relay that injects faults.

Nothing wrong is ever delivered, commands arrive exactly once and in order, and the
counters account for every fault.
"""

from __future__ import annotations

import json
import socket
import subprocess
import time

import pytest

import cmmwire
from tests.protocol.conftest import MP_DIR, PROTOCOL_DIR
from tests.protocol.faults import FaultyPipe

FAULTY = {"drop": 0.03, "flip": 0.03, "drop_byte": 0.02, "truncate": 0.02, "duplicate": 0.03,
          "reorder": 0.03, "garbage": 0.03, "oversize": 0.01}


def run_session(micropython, faults: dict, n_commands: int, n_states: int, seed: int):
    srv = socket.create_server(("127.0.0.1", 0))
    port = srv.getsockname()[1]
    peer = subprocess.Popen([micropython, str(MP_DIR / "peer_controller.py"), str(port), str(PROTOCOL_DIR),
                             str(n_states)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        srv.settimeout(10)
        conn, _ = srv.accept()
        conn.setblocking(False)
        h2c, c2h = FaultyPipe(seed, faults), FaultyPipe(seed + 1, faults)
        host = cmmwire.HostLink(session=seed & 0xFFFF)
        t0 = time.monotonic()
        now_us = lambda: int((time.monotonic() - t0) * 1e6)  # noqa: E731
        received, results, seqs = [], {}, {}
        next_cmd, last_identify, quiet_since = 0, -1.0, None
        deadline = t0 + 60
        while time.monotonic() < deadline:
            t = time.monotonic()
            if host.identity is None and t - last_identify > 0.1:
                host.connect()
                last_identify = t
            if host.identity is not None:
                while next_cmd < n_commands and host.sender.in_flight() < 8:
                    seqs[host.command("segment", segment_id=next_cmd, start_tick=0, duration_us=1000,
                                      accel_us=0, decel_us=0, steps=[next_cmd, 0, 0], flags=0)] = next_cmd
                    next_cmd += 1
            data = h2c(host.data_to_send(now_us()))
            if data:
                conn.sendall(data)
            try:
                incoming = conn.recv(65536)
            except BlockingIOError:
                incoming = b""
            for msg in host.receive_data(c2h(incoming), now_us()):
                received.append(msg)
            for seq, code in host.results():
                assert seq not in results, "a result came twice"
                results[seq] = code
            if len(results) == n_commands and not incoming:
                quiet_since = quiet_since or t
                if t - quiet_since > 0.5:
                    break
            else:
                quiet_since = None
            time.sleep(0.0005)
        conn.sendall(h2c.flush())
        for msg in host.receive_data(c2h.flush(), now_us()):
            received.append(msg)
        time.sleep(0.2)
        conn.close()
        out, err = peer.communicate(timeout=20)
        assert peer.returncode == 0, err
        report = json.loads(out.strip().splitlines()[-1])
        return host, received, results, seqs, report, h2c, c2h
    finally:
        if peer.poll() is None:
            peer.kill()
        srv.close()


def check_states(received):
    """Every state the host got is one the peer sent, in order, none twice."""
    states = [m for m in received if m.name == "state"]
    ticks = [m.tick for m in states]
    assert ticks == sorted(set(ticks))
    for m in states:
        k = m.tick // 1000
        assert m.tick == 1000 * k and m.steps == [k, -k, 2 * k]
    return len(states)


@pytest.mark.parametrize("seed", [11, 12])
def test_conformance_with_injected_faults(micropython, seed):
    n = 300
    host, received, results, seqs, report, h2c, c2h = run_session(micropython, FAULTY, n, 400, seed)
    # host -> controller: exactly once, in order, each result back exactly once
    assert report["delivered"] == list(range(n))
    assert len(results) == n and set(results.values()) == {0}
    assert sorted(seqs[s] for s in results) == list(range(n))
    # controller -> host: nothing wrong delivered
    got = check_states(received)
    assert got < report["states"] == 400
    s = host.all_stats()
    # the counters account for every fault on the controller -> host direction
    in_sequence = s["rx_frames"] - s["duplicates"] - s["late"]
    last_seq = host.rx_seq  # every frame counts: acks (never handed to the caller) may come after the last state
    assert in_sequence + s["lost"] == last_seq + 1
    p = report["stats"]
    trailing = p["tx_frames_total"] - 1 - last_seq  # lost after the last one seen
    destroyed = sum(c2h.count[k] for k in ("drop", "flip", "drop_byte", "truncate", "reorder"))
    # frames the controller queued that never reached the relay: sent after the host stopped reading
    # (a controller the scheduler starved past the host's half second of quiet: one, twice in a busy suite)
    unsent = p["tx_frames"] - c2h.frames
    assert unsent >= 0, (p["tx_frames"], c2h.frames)
    # and the frames the controller itself dropped for want of room (a starved peer's queue fills)
    assert s["lost"] + trailing == destroyed + p["tx_dropped"] + unsent, (s["lost"], trailing, destroyed, unsent, p)
    assert s["duplicates"] == c2h.count["duplicate"]
    assert s["late"] == c2h.count["reorder"]
    assert s["oversize"] == c2h.count["oversize"]
    damaged = c2h.count["flip"] + c2h.count["drop_byte"] + c2h.count["truncate"] + c2h.count["garbage"]
    assert host.decoder.rejected() >= damaged > 0
    # host -> controller: the controller saw the damage too and suppressed the duplicates
    rejected = sum(p[k] for k in cmmwire.framing.REJECTS)
    assert rejected >= h2c.count["flip"] + h2c.count["drop_byte"] + h2c.count["truncate"] \
        + h2c.count["garbage"] and p["oversize"] == h2c.count["oversize"]
    assert p["duplicates"] >= h2c.count["duplicate"] > 0
    assert p["delivered"] == n
    assert host.sender.stats["retransmits"] > 0


def test_clean_link_loses_nothing(micropython):
    host, received, results, seqs, report, h2c, c2h = run_session(micropython, {}, 100, 200, 3)
    assert report["delivered"] == list(range(100))
    assert check_states(received) == 200
    s = host.all_stats()
    assert s["lost"] == s["late"] == s["duplicates"] == host.decoder.rejected() == 0
    assert report["stats"]["tx_frames_total"] == host.rx_seq + 1
