"""Reliable delivery in-process: commands exactly once, in order, and the controller's events
exactly once, under any schedule of losses."""

from __future__ import annotations

import random
from pathlib import Path

from hypothesis import given, settings
from hypothesis import strategies as st

import cmmwire
from cmmwire.reliable import EVENT_RING, EventReceiver, Receiver, Sender, seq_diff
from cmmwire.table import NO_RESULT

IDENTITY = {"tick_hz": 1_000_000, "loop_hz": 1000, "step_fm": [99_218_750] * 3, "window": 8,
            "max_payload": 240, "config_crc": 0, "board": "test", "build": "test", "boot": 1, "reset": ""}


def test_seq_diff_wraps():
    assert seq_diff(0, 0xFFFF) == 1 and seq_diff(0xFFFF, 0) == -1 and seq_diff(5, 3) == 2


def run_link(rng, n, p_loss_h2c, p_loss_c2h, p_dup, start_seq=0, rounds=4000):
    host = cmmwire.HostLink(session=rng.randrange(65536), rto_us=2000)
    host.sender.next_seq = start_seq
    ctl = cmmwire.ControllerLink(IDENTITY)
    ctl.receiver.expected = start_seq
    ctl.session = host.session
    host.identity = "skip handshake"
    delivered = []

    def handler(msg):
        delivered.append(msg.segment_id)
        return msg.segment_id % 5  # a result code the host must get back for this very command

    seqs = {host.command("segment", segment_id=i, start_tick=0, duration_us=1, accel_us=0, decel_us=0,
                         steps=[i, 0, 0], flags=0): i for i in range(n)}
    results = {}
    now = 0
    for _ in range(rounds):
        now += 10_000  # one exchange per 10 ms: a retransmit timeout passes in a few rounds
        frames = host.data_to_send(now).split(b"\x00\x00")
        for f in frames:
            if f and rng.random() >= p_loss_h2c:
                copies = 2 if rng.random() < p_dup else 1
                for _ in range(copies):
                    ctl.receive_data(b"\x00" + f.strip(b"\x00") + b"\x00", handler)
        back = ctl.data_to_send()
        for f in back.split(b"\x00\x00"):
            if f and rng.random() >= p_loss_c2h:
                host.receive_data(b"\x00" + f.strip(b"\x00") + b"\x00", now)
        for seq, code in host.results():
            assert seq not in results
            results[seq] = code
        if len(results) == n:
            break
    return delivered, results, seqs, host, ctl


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32), st.floats(0, 0.4), st.floats(0, 0.4), st.floats(0, 0.3),
       st.sampled_from([0, 65530]))
def test_exactly_once_in_order_under_loss(seed, p1, p2, pdup, start):
    delivered, results, seqs, host, ctl = run_link(random.Random(seed), 40, p1, p2, pdup, start)
    assert delivered == list(range(40))
    assert {seqs[s]: c for s, c in results.items()} == {i: i % 5 for i in range(40)}
    assert not host.sender.unacked and not host.sender.waiting


def test_window_bounds_frames_in_flight():
    s = Sender(window=4)
    for _ in range(10):
        s.queue(lambda seq: bytes([seq]))
    assert len(s.poll(0)) == 4 and len(s.unacked) == 4 and len(s.waiting) == 6
    assert s.poll(100) == []  # nothing new until an ack, no retransmit before the timeout
    again = s.poll(10**6)
    assert len(again) == 4 and s.stats["retransmits"] == 4


def test_sender_gives_up_after_max_tries_and_the_give_up_time():
    s = Sender(window=2, rto_us=1000, max_tries=3, give_up_us=2_500_000)
    s.queue(lambda seq: b"x")
    t = 0
    for _ in range(3):  # three tries in 2 s: not yet, however many
        s.poll(t)
        t += 10**6
    assert not s.failed
    for _ in range(2):
        s.poll(t)
        t += 10**6
    assert s.failed


def test_a_short_round_trip_does_not_shorten_the_give_up_time():
    """A few ms of measured round trip make the timeouts short: eight of them back off through about
    a second; the link still waits out a busy host's stall of a few seconds."""
    s = Sender(window=2, rto_us=5000)
    s.queue(lambda seq: b"x")
    t = 0
    while t < 4_900_000:
        s.poll(t)
        t += 5000
    assert not s.failed and s.unacked[0][4] > 8
    while t < 6_100_000:  # the next retransmission after 5 s (at most one backed-off second later)
        s.poll(t)
        t += 5000
    assert s.failed


def test_receiver_classifies_duplicates_and_gaps():
    r = Receiver()
    assert r.classify(0) == Receiver.DELIVER
    r.delivered(0)
    assert r.classify(0) == Receiver.DUPLICATE and r.classify(2) == Receiver.AHEAD
    assert r.ack() == {"last": 0, "codes": [0]}
    assert r.stats == {"delivered": 1, "duplicates": 1, "out_of_order": 1}


def test_urgent_command_acts_at_once_and_only_once():
    ctl = cmmwire.ControllerLink(IDENTITY)
    ran = []

    def handler(msg):
        ran.append((msg.name, msg.seq))
        return 0

    jog = cmmwire.encode("jog", 0, {"speed": [1, 1, 1], "duration_ms": 5})
    estop = cmmwire.encode("estop", 1, {"reason": 1})
    ctl.receive_data(estop, handler)  # jog 0 was lost: e-stop 1 arrives ahead of sequence
    assert ran == [("estop", 1)]
    ctl.receive_data(estop, handler)  # a duplicate of it changes nothing
    ctl.receive_data(jog + estop, handler)  # retransmission in order
    assert ran == [("estop", 1), ("jog", 0)]
    assert ctl.receiver.expected == 2


def run_events(rng, n, p_loss_h2c, p_loss_c2h, every=10, rounds=3000, blackout=()):
    """The controller raises ``n`` move_done events, one every ``every`` 10-ms rounds, beside a
    state each round; frames are lost with the given probabilities (all controller frames in
    the ``blackout`` rounds). Returns the segment ids the host application got, and the host."""
    host, ctl = cmmwire.HostLink(session=7, rto_us=2000), cmmwire.ControllerLink(IDENTITY)
    ctl.event("fault", {"code": 1, "tick": 0, "detail": 0, "text": "before the host came"})
    host.connect()
    ctl.receive_data(host.data_to_send(0), lambda msg: 0)
    host.receive_data(ctl.data_to_send(), 0)  # the handshake: the identity names the newest event
    got, now = [], 0
    for r in range(rounds):
        now += 10_000
        if r % every == 0 and r // every < n:
            ctl.event("move_done", {"segment_id": r // every, "tick": r, "steps": [0, 0, 0], "reason": 0})
        ctl.send("state", {"tick": r, "steps": [0, 0, 0], "flags": 0, "queue": 0, "segment_id": 0,
                           "event_seq": ctl.event_seq})
        for f in host.data_to_send(now).split(b"\x00\x00"):
            if f and rng.random() >= p_loss_h2c:
                ctl.receive_data(b"\x00" + f.strip(b"\x00") + b"\x00", lambda msg: 0)
        for f in ctl.data_to_send().split(b"\x00\x00"):
            if f and r not in blackout and rng.random() >= p_loss_c2h:
                got += [m.segment_id for m in host.receive_data(b"\x00" + f.strip(b"\x00") + b"\x00", now)
                        if m.name == "move_done"]
        assert host.results() == []  # the link's own asks never reach the application
        if r // every >= n and not host.events.missing():
            break
    return got, host


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32), st.floats(0, 0.4), st.floats(0, 0.4))
def test_every_event_arrives_once_under_loss(seed, p1, p2):
    got, host = run_events(random.Random(seed), 30, p1, p2)
    assert sorted(got) == list(range(30))  # each once: copies of resent events are dropped
    s = host.all_stats()
    assert s["events"] == 30 and s["events_lost"] == 0 and not host.events.missing()


def test_an_event_gone_from_the_ring_is_counted_lost_and_the_rest_recovered():
    n_dark = EVENT_RING + 4  # the host hears nothing while this many events are raised, one per round
    got, host = run_events(random.Random(3), n_dark + 5, 0.0, 0.0, every=1, blackout=range(1, 1 + n_dark))
    s = host.all_stats()
    lost = s["events_lost"]  # at least those pushed out before the first word; more leave while asking
    assert n_dark - EVENT_RING < lost <= n_dark - EVENT_RING + 2 and s["event_asks"] >= 1
    assert sorted(got) == [0] + list(range(1 + lost, n_dark + 5))  # the rest all recovered, each once
    assert not host.events.missing()


def test_event_receiver_ignores_events_before_the_connection_and_asks_once_per_interval():
    ev = EventReceiver(resend_after_us=50_000)
    ev.on_newest(100)  # the first state: events up to 100 were someone else's
    assert not ev.missing() and ev.resend_from(0) is None
    assert ev.on_event(103) and ev.missing()  # 101 and 102 lost
    assert ev.resend_from(10) == 101 and ev.resend_from(20) is None and ev.resend_from(60_010) == 101
    assert ev.on_event(101) and not ev.on_event(103) and ev.resend_from(60_020) == 102
    assert ev.on_event(102) and not ev.missing() and ev.next == 104
    assert ev.stats == {"events": 3, "event_copies": 1, "event_asks": 3, "events_lost": 0}


def test_a_restart_within_64_frames_is_seen_in_the_heartbeat_reply():
    host = cmmwire.HostLink(session=9)
    first = cmmwire.ControllerLink(IDENTITY)
    host.connect()
    first.receive_data(host.data_to_send(0), lambda msg: 0)
    host.receive_data(first.data_to_send(), 0)
    beat = cmmwire.encode("heartbeat", 0, {"nonce": 1})
    first.receive_data(beat, lambda msg: first.reply_heartbeat(msg, 10))
    host.receive_data(first.data_to_send(), 0)
    assert host.identity is not None and host.stats["resyncs"] == 0
    again = cmmwire.ControllerLink(dict(IDENTITY, boot=IDENTITY["boot"] + 1))  # power cycled: frame counter at 0
    again.receive_data(beat, lambda msg: again.reply_heartbeat(msg, 20))
    host.receive_data(again.data_to_send(), 0)
    assert host.stats["resyncs"] == 1 and host.stats["late"] == 1  # a frame counter only 2 back: not a jump


def test_an_ack_without_a_result_code_fails_closed():
    s = Sender(window=8)
    for _ in range(3):
        s.queue(lambda seq: b"frame%d" % seq)
    s.poll(0)
    s.on_ack(2, [0], 1000)  # covers 0, 1 and 2 but only names 2's code
    assert s.take_results() == [(0, NO_RESULT), (1, NO_RESULT), (2, 0)]
    assert cmmwire.ERRORS[NO_RESULT].startswith("acknowledged without a result code")


def test_the_spec_names_every_constant_with_its_value():
    from cmmwire import table

    spec = (Path(__file__).resolve().parents[2] / "protocol" / "SPEC.md").read_text()
    for name, value in vars(table).items():
        if name.split("_")[0] in ("STATE", "SEGMENT", "DONE"):
            assert f"| `{name}` | 0x{value:04x} |" in spec, name
    assert "`A[252]` (0xFE)" in spec  # the full block's code, as the encoder writes it


def test_a_whole_command_with_a_malformed_payload_is_refused_by_its_number():
    import struct
    from binascii import crc32

    from cmmwire.framing import HEADER, whiten
    from cmmwire.stuffing import stuff
    from cmmwire.table import C2H, E_PAYLOAD

    ctrl = cmmwire.ControllerLink({"boot": 1})
    body = struct.pack(HEADER, cmmwire.PROTOCOL_VERSION, cmmwire.BY_NAME["clear_fault"].id, 0)  # its u8 missing
    frame = b"\x00" + stuff(whiten(body + struct.pack("<I", crc32(body)))) + b"\x00"
    handled = []
    ctrl.receive_data(frame + cmmwire.encode("clear_fault", 1, {"code": 0}), lambda m: handled.append(m.name) or 0)
    acks = [m for m in cmmwire.Decoder(accept=C2H).feed(ctrl.data_to_send()) if m.name == "ack"]
    assert handled == ["clear_fault"] and acks[-1].last == 1 and acks[-1].codes == [E_PAYLOAD, 0], acks
    assert ctrl.decoder.stats["bad_payload"] == 1 and ctrl.decoder.stats["rx_frames"] == 1


def test_a_host_that_does_not_read_costs_frames_counted_never_the_controllers_memory():
    """The controller's transmit queue is one buffer allocated at start: while the line takes nothing,
    frames beyond it are dropped and counted, their numbers used all the same, so the host counts them
    lost; once the line drains, frames flow again and events come back through resend_events."""
    host, ctl = cmmwire.HostLink(session=7), cmmwire.ControllerLink(IDENTITY, tx_bytes=512)
    host.connect()
    ctl.receive_data(host.data_to_send(0), lambda msg: 0)
    host.receive_data(ctl.data_to_send(), 0)
    assert host.identity is not None
    state = {"tick": 0, "steps": [0, 0, 0], "flags": 0, "queue": 0, "segment_id": 0, "event_seq": 0}
    sent = [ctl.send("state", state) for _ in range(100)]  # nobody writes the queue out meanwhile
    assert ctl.pending() <= 512 and sent.count(True) == ctl.pending() // len(cmmwire.encode("state", 0, state))
    assert ctl.stats["tx_dropped"] == sent.count(False) > 80, ctl.stats
    ctl.event("fault", {"code": 1, "tick": 0, "detail": 0, "text": "dead-man timeout"})  # dropped, kept in the ring
    queued = bytes(ctl.output())
    ctl.sent(10)  # a line that took ten bytes: the rest stays, in order
    assert bytes(ctl.output()) == queued[10:] and ctl.pending() == len(queued) - 10
    got = host.receive_data(queued[:10] + ctl.data_to_send(), 1000)
    ctl.send("state", dict(state, event_seq=ctl.event_seq))
    got += host.receive_data(ctl.data_to_send(), 2000)
    assert host.all_stats()["lost"] == ctl.stats["tx_dropped"], (host.all_stats(), ctl.stats)
    # the state names an event the host has not seen: it asks, and the fault comes again from the ring
    ctl.receive_data(host.data_to_send(3000), lambda msg: 0)
    got += host.receive_data(ctl.data_to_send(), 4000)
    assert [m.text for m in got if m.name == "fault"] == ["dead-man timeout"], [m.name for m in got]
